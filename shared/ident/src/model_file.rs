//! The model file: the identification result the controller loads (SPEC §5, last paragraph).
//!
//! One TOML file carries everything the ARC/SMC controllers assume about the plant — nominal
//! γ1..γ5 and the bounds Ωγ their projection keeps γ̂ in, the valve compensation with its
//! spread, the offset d the controller subtracts from the angle — plus where it came from and
//! how well it fitted, so a run can always be traced back to its recording. It is loaded through
//! `frsba_config::load`, so a hand-edited file with bounds that exclude their nominal value is
//! rejected with the file, the field and the value named.
//!
//! γ = [a0, a1, b0, γ4, γ4·udz] (Eq. 10) in the form only identified quantities enter
//! (`frsba_control::model` says why): the bench measures, per valve, the lumped gain
//! κ = R·T·Cf·Av/(Sp·V) with its interval (`[pneumatic]`; Cf·Av and V cannot be told apart
//! from pressure) and kv, udz (`[valve]`). The controller's flow term is f = κ̂·φ with κ̂ the
//! nominal κ, so γ4 = kv·κ/κ̂: nominal kv, bounds kv's times κ's relative interval, the wider
//! valve's, γ4 ∈ [kv_min·min_v(κ_min/κ̂), kv_max·max_v(κ_max/κ̂)]; γ5 = γ4·udz with the product
//! of the (positive) bounds.
//!
//! a0, a1 and b0 are positive for every actuator (a stable second-order system with a positive
//! gain), and the controller divides by them. Their ±kσ interval need not be: a wide one (many
//! σ, a short or weakly exciting record) reaches below zero. Such an interval end says only that
//! the data do not bound the parameter on that side, so it is left out of Ωγ, the bound there
//! stays at the point estimates', and `meta.warnings` records why, with the settings that set
//! the interval's width (the caller names them) — instead of a file its own validation refuses.
//!
//! Whatever else widened the bounds (a segment's estimate, bounds the caller passes, a noisy
//! bench condition), every lower bound of a quantity that is positive for every actuator —
//! a0, a1, b0, the valve gain kv and each valve's pneumatic gain κ — is kept at or above a
//! physical floor, [`PHYSICAL_FLOOR_FRACTION`] of its nominal value, and the dead zone udz
//! (and with it γ5 = γ4·udz) at or above 0; each clip is a warning in `meta.warnings` naming
//! the field, the value it replaced and the floor. γ4 = kv·κ/κ̂ then stays > 0 with kv and κ,
//! and is held at the same floor itself.
//! A nominal value of the wrong sign is not clipped: that estimate is not an actuator, and the
//! file is refused.

use std::path::Path;

use frsba_config::{Invalid, Validate, bounds_contain, finite, in_range, non_negative, positive};
use serde::{Deserialize, Serialize};

use crate::IdentError;
use crate::options::SignalHold;
use crate::srivc::{Identified, Interval, ParamBounds};
use crate::tf::TfModel;
use crate::valve::{Spread, ValveCompensation};

/// The lowest lower bound of a0, a1, b0, kv, each valve's κ and γ4, as a fraction of the
/// nominal value.
///
/// Only a bound the data leave open is clipped (an interval reaching below zero is already left
/// out; this catches a segment estimate or a caller's bound near zero), so the floor decides how
/// far below the measured actuator the controller's Ωγ may reach. The control law divides by
/// b0 and γ4 and its robust terms grow with the width of Ωγ, so the floor must be > 0 and not
/// far from the data; one tenth admits an actuator an order of magnitude softer, weaker or less
/// damped than the one that produced the fit — wider than any estimate of the study's segments
/// (their spread is a few per cent to tens of per cent) — and keeps 1/b0 and 1/γ4 within 10× of
/// the nominal.
pub const PHYSICAL_FLOOR_FRACTION: f64 = 0.1;

/// The whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelFile {
    pub meta: ModelMeta,
    pub transfer_function: TransferFunctionEntry,
    pub gamma: GammaBounds,
    pub valve: ValveEntry,
    pub pneumatic: PneumaticEntry,
}

/// `[meta]`: provenance, fit figures and the range of the data the model is valid for.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelMeta {
    /// When the file was made (the caller's string; identification reads no clock).
    pub created: String,
    /// What data it came from (recording name, seed, ...).
    pub source: String,
    /// NRMSE fit on the estimation data, %.
    pub fit_estimation_pct: f64,
    /// How the pressure moved between samples when the model was identified (`"foh"` or
    /// `"zoh"`): simulate the model with this hold to reproduce the fits. Files written before
    /// the field existed read as `"foh"`.
    #[serde(default)]
    pub input_hold: SignalHold,
    pub pressure_min_kpa: f64,
    pub pressure_max_kpa: f64,
    pub angle_min_deg: f64,
    pub angle_max_deg: f64,
    /// What the identification changed to make the bounds physical (an interval end left out
    /// of Ωγ), with the settings that led there. Empty (and absent from the file) normally.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// NRMSE fits on held-out records, %.
    pub fit_validation_pct: Vec<NamedFit>,
}

/// One validation figure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NamedFit {
    pub name: String,
    pub pct: f64,
}

/// An estimate with its 99.7 % interval.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Estimate {
    pub value: f64,
    pub ci_low: f64,
    pub ci_high: f64,
}

impl From<&Interval> for Estimate {
    fn from(i: &Interval) -> Self {
        Self {
            value: i.value,
            ci_low: i.ci_low,
            ci_high: i.ci_high,
        }
    }
}

/// A nominal value with the bounds the controller assumes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Bounded {
    pub nominal: f64,
    pub min: f64,
    pub max: f64,
}

impl From<&Spread> for Bounded {
    fn from(s: &Spread) -> Self {
        Self {
            nominal: s.mean,
            min: s.min,
            max: s.max,
        }
    }
}

/// `[transfer_function]`: θ = b0/(s² + a1·s + a0)·Pv + offset_deg from the estimation data.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransferFunctionEntry {
    /// 1/s.
    pub a1: Estimate,
    /// 1/s².
    pub a0: Estimate,
    /// deg/(kPa·s²).
    pub b0: Estimate,
    /// deg; the controller uses x1 = θ − offset_deg.
    pub offset_deg: Estimate,
}

/// `[gamma]`: Eq. 10's parameters with the bounds Ωγ.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GammaBounds {
    /// a0, 1/s².
    pub gamma1: Bounded,
    /// a1, 1/s.
    pub gamma2: Bounded,
    /// b0, deg/(kPa·s²).
    pub gamma3: Bounded,
    /// R·T·kv/(Sp·V), kPa/kg.
    pub gamma4: Bounded,
    /// γ4·udz, kPa/kg.
    pub gamma5: Bounded,
}

/// `[valve]`: the compensation v = kv(u − udz) (Eq. 8), means and spread over conditions.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ValveEntry {
    pub kv: Bounded,
    pub udz: Bounded,
    /// Smallest duty that opens the valve (minimum-pulse rule).
    pub u_min: Bounded,
    /// Duty from which the valve stays open.
    pub u_sat: Bounded,
}

/// `[pneumatic]`: each valve's lumped gain κ = R·T·Cf·Av/(Sp·V) from the bench's measured
/// pressure, with its interval (the spread over the conditions, each widened by its noise),
/// and the temperature its flow shape φ was evaluated at — the controller's f = κ̂·φ must use
/// the same T (κ absorbs √(T/T_true)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PneumaticEntry {
    /// K.
    pub temperature_k: f64,
    /// κ of the charging valve, kPa·m²/kg.
    pub charge_kappa_kpa_m2_kg: Bounded,
    /// κ of the exhaust valve, kPa·m²/kg.
    pub exhaust_kappa_kpa_m2_kg: Bounded,
}

impl PneumaticEntry {
    /// The ratios [smallest, largest] of a valve's κ bound to its nominal, over both valves:
    /// what γ4's bounds take from κ.
    pub fn relative_bounds(&self) -> [f64; 2] {
        let (c, e) = (&self.charge_kappa_kpa_m2_kg, &self.exhaust_kappa_kpa_m2_kg);
        [
            (c.min / c.nominal).min(e.min / e.nominal),
            (c.max / c.nominal).max(e.max / e.nominal),
        ]
    }
}

impl From<&crate::pneumatic::KappaEstimate> for Bounded {
    fn from(k: &crate::pneumatic::KappaEstimate) -> Self {
        Self {
            nominal: k.nominal,
            min: k.min,
            max: k.max,
        }
    }
}

/// The range of the identification data (the model's domain of validity).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DataRanges {
    pub pressure_min_kpa: f64,
    pub pressure_max_kpa: f64,
    pub angle_min_deg: f64,
    pub angle_max_deg: f64,
}

impl DataRanges {
    /// Min and max of a pressure record (kPa) and an angle record (deg); `None` if either is
    /// empty or holds a non-finite value.
    pub fn from_records(pressure_kpa: &[f64], angle_deg: &[f64]) -> Option<Self> {
        fn range(x: &[f64]) -> Option<(f64, f64)> {
            if x.is_empty() || x.iter().any(|v| !v.is_finite()) {
                return None;
            }
            Some(
                x.iter()
                    .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
                        (lo.min(v), hi.max(v))
                    }),
            )
        }
        let (p0, p1) = range(pressure_kpa)?;
        let (a0, a1) = range(angle_deg)?;
        Some(Self {
            pressure_min_kpa: p0,
            pressure_max_kpa: p1,
            angle_min_deg: a0,
            angle_max_deg: a1,
        })
    }
}

impl ModelFile {
    /// Assemble the file from the identification pieces. Pure: `created` is the caller's.
    ///
    /// γ1..γ3 take their nominal from `identified` and their bounds from `bounds` widened to
    /// hold `identified`'s own interval, but for an interval end at or below zero, which is left
    /// out with a warning in `meta.warnings` naming `interval_settings` (what set the
    /// intervals' width, e.g. `ident.toml srivc.interval_sigmas = 3`); γ4, γ5 and `[valve]`
    /// follow from `valve` and `pneumatic` (module docs). The result is validated like a loaded
    /// file.
    pub fn from_identification(
        created: &str,
        source: &str,
        identified: &Identified,
        bounds: &ParamBounds,
        fit_validation_pct: &[NamedFit],
        ranges: &DataRanges,
        valve: &ValveCompensation,
        pneumatic: &PneumaticEntry,
        interval_settings: &str,
    ) -> Result<Self, IdentError> {
        let (b, mut warnings) = physical_bounds(bounds, identified, interval_settings);
        let m = &identified.model;
        let (kv, udz) = physical_valve(valve, &mut warnings);
        let pneumatic = &physical_pneumatic(pneumatic, &mut warnings);
        let [f_low, f_high] = pneumatic.relative_bounds();
        let mut gamma4 = Bounded {
            nominal: kv.nominal,
            min: f_low * kv.min,
            max: f_high * kv.max,
        };
        // Each factor at its floor would put γ4 at the floor squared.
        if let Some(w) = clip_to_floor("gamma.gamma4", "γ4", gamma4.nominal, &mut gamma4.min) {
            warnings.push(w);
        }
        let gamma5 = Bounded {
            nominal: gamma4.nominal * udz.nominal,
            min: gamma4.min * udz.min,
            max: gamma4.max * udz.max,
        };
        let file = Self {
            meta: ModelMeta {
                created: created.to_string(),
                source: source.to_string(),
                fit_estimation_pct: identified.fit_pct,
                input_hold: identified.input_hold,
                pressure_min_kpa: ranges.pressure_min_kpa,
                pressure_max_kpa: ranges.pressure_max_kpa,
                angle_min_deg: ranges.angle_min_deg,
                angle_max_deg: ranges.angle_max_deg,
                warnings,
                fit_validation_pct: fit_validation_pct.to_vec(),
            },
            transfer_function: TransferFunctionEntry {
                a1: (&identified.a1).into(),
                a0: (&identified.a0).into(),
                b0: (&identified.b0).into(),
                offset_deg: (&identified.offset).into(),
            },
            gamma: GammaBounds {
                gamma1: Bounded {
                    nominal: m.a0,
                    min: b.min.a0,
                    max: b.max.a0,
                },
                gamma2: Bounded {
                    nominal: m.a1,
                    min: b.min.a1,
                    max: b.max.a1,
                },
                gamma3: Bounded {
                    nominal: m.b0,
                    min: b.min.b0,
                    max: b.max.b0,
                },
                gamma4,
                gamma5,
            },
            valve: ValveEntry {
                kv,
                udz,
                u_min: (&valve.u_min).into(),
                u_sat: (&valve.u_sat).into(),
            },
            pneumatic: *pneumatic,
        };
        file.validate().map_err(IdentError::ModelInvalid)?;
        Ok(file)
    }

    /// Write as TOML.
    pub fn save(&self, path: &Path) -> Result<(), IdentError> {
        let body = toml::to_string(self)?;
        let text = format!(
            "# frsba model file, written by frsba-ident: the identified plant model and the\n\
             # bounds the controller assumes. Units: deg, kPa gauge, s, kg, m², K; γ4, γ5\n\
             # dimensionless, κ in kPa·m²/kg.\n\n{body}"
        );
        frsba_config::private::write(path, text).map_err(|source| IdentError::Write {
            path: path.to_path_buf(),
            source,
        })
    }

    /// Read, parse and validate; errors name the file, the field and the value. A file
    /// written before the valves' gains were measured (no `[pneumatic]`) is refused as such.
    pub fn load(path: &Path) -> Result<Self, IdentError> {
        if let Ok(text) = std::fs::read_to_string(path)
            && let Ok(table) = text.parse::<toml::Table>()
            && !table.contains_key("pneumatic")
        {
            return Err(IdentError::ModelFileWithoutPneumatic {
                path: path.to_path_buf(),
            });
        }
        Ok(frsba_config::load::<Self>(path)?)
    }

    /// The nominal transfer function.
    pub fn nominal_model(&self) -> TfModel {
        let tf = &self.transfer_function;
        TfModel::new(tf.a1.value, tf.a0.value, tf.b0.value, tf.offset_deg.value)
    }

    fn gammas(&self) -> [&Bounded; 5] {
        let g = &self.gamma;
        [&g.gamma1, &g.gamma2, &g.gamma3, &g.gamma4, &g.gamma5]
    }

    /// Nominal [γ1, …, γ5].
    pub fn gamma_nominal(&self) -> [f64; 5] {
        self.gammas().map(|b| b.nominal)
    }

    /// Lower bounds γmin.
    pub fn gamma_min(&self) -> [f64; 5] {
        self.gammas().map(|b| b.min)
    }

    /// Upper bounds γmax.
    pub fn gamma_max(&self) -> [f64; 5] {
        self.gammas().map(|b| b.max)
    }
}

/// `bounds` widened to hold `id` and its interval, without the interval ends of a0, a1 and b0
/// at or below zero; one warning per end left out (module docs).
fn physical_bounds(
    bounds: &ParamBounds,
    id: &Identified,
    interval_settings: &str,
) -> (ParamBounds, Vec<String>) {
    // TfModel's array order: [a1, a0, b0, offset]; the offset may have either sign.
    let intervals = [&id.a1, &id.a0, &id.b0, &id.offset];
    let names = [("a1", "gamma2"), ("a0", "gamma1"), ("b0", "gamma3")];
    let mut lows = intervals.map(|i| i.ci_low);
    let mut dropped = [false; 3];
    for i in 0..3 {
        if lows[i] <= 0.0 {
            lows[i] = intervals[i].value;
            dropped[i] = true;
        }
    }
    let mut b = *bounds;
    b.include_model(&id.model)
        .include_model(&TfModel::from_array(lows))
        .include_model(&TfModel::from_array(intervals.map(|i| i.ci_high)));
    let mut min = b.min.as_array();
    let mut warnings: Vec<String> = (0..3)
        .filter(|&i| dropped[i])
        .map(|i| {
            let (param, gamma) = names[i];
            let iv = intervals[i];
            let sigmas = (iv.value - iv.ci_low) / iv.std;
            format!(
                "gamma.{gamma}.min: the interval of {param}, {:.4} - {sigmas:.3} σ (σ = {:.4}), \
                 reaches {:.4}, but {param} > 0 for every actuator: that end is left out of Ωγ \
                 and the bound is the smallest point estimate, {:.4} ({interval_settings})",
                iv.value, iv.std, iv.ci_low, min[i]
            )
        })
        .collect();
    let nominal = id.model.as_array();
    for i in 0..3 {
        let (param, gamma) = names[i];
        if let Some(w) = clip_to_floor(&format!("gamma.{gamma}"), param, nominal[i], &mut min[i]) {
            warnings.push(w);
        }
    }
    b.min = TfModel::from_array(min);
    (b, warnings)
}

/// Raise `min` to [`PHYSICAL_FLOOR_FRACTION`] of `nominal` if it lies below (or is not a
/// number); the warning names `field`. A `nominal` that is not > 0 is left to the validation.
fn clip_to_floor(field: &str, param: &str, nominal: f64, min: &mut f64) -> Option<String> {
    if !(nominal.is_finite() && nominal > 0.0) {
        return None;
    }
    let floor = PHYSICAL_FLOOR_FRACTION * nominal;
    if *min >= floor {
        return None;
    }
    let was = *min;
    *min = floor;
    Some(format!(
        "{field}.min: the bounds reached {was:.6}, below the physical floor \
         {PHYSICAL_FLOOR_FRACTION} × nominal {nominal:.6} = {floor:.6} ({param} > 0 for every \
         actuator): clipped to {floor:.6}"
    ))
}

/// Each valve's κ with its lower bound at its physical floor, one warning per clip.
fn physical_pneumatic(pneumatic: &PneumaticEntry, warnings: &mut Vec<String>) -> PneumaticEntry {
    let mut p = *pneumatic;
    for (field, kappa) in [
        (
            "pneumatic.charge_kappa_kpa_m2_kg",
            &mut p.charge_kappa_kpa_m2_kg,
        ),
        (
            "pneumatic.exhaust_kappa_kpa_m2_kg",
            &mut p.exhaust_kappa_kpa_m2_kg,
        ),
    ] {
        if let Some(w) = clip_to_floor(field, "κ", kappa.nominal, &mut kappa.min) {
            warnings.push(w);
        }
    }
    p
}

/// The valve gain and dead zone the model file keeps: kv's lower bound at its physical floor,
/// udz (nominal and bounds) at or above 0, one warning per clip (module docs).
fn physical_valve(valve: &ValveCompensation, warnings: &mut Vec<String>) -> (Bounded, Bounded) {
    let mut kv: Bounded = (&valve.kv).into();
    if let Some(w) = clip_to_floor("valve.kv", "kv", kv.nominal, &mut kv.min) {
        warnings.push(w);
    }
    let mut udz: Bounded = (&valve.udz).into();
    for (what, v) in [("nominal", &mut udz.nominal), ("min", &mut udz.min)] {
        if *v < 0.0 {
            warnings.push(format!(
                "valve.udz.{what}: the bench measured a dead zone of {v:.6}, below 0 (the valve \
                 closes later than it opens, so a short pulse passes more than its share); the \
                 compensation and γ5 = γ4·udz assume udz >= 0: clipped to 0, so the controller \
                 commands up to {:.6} of duty more than needed and its feedback takes that up",
                -*v
            ));
            *v = 0.0;
        }
    }
    udz.max = udz.max.max(udz.nominal);
    (kv, udz)
}

fn bounded(field: &str, b: &Bounded) -> Result<(), Invalid> {
    bounds_contain(field, b.min, b.nominal, b.max)
}

impl Validate for ModelMeta {
    fn validate(&self) -> Result<(), Invalid> {
        finite("fit_estimation_pct", self.fit_estimation_pct)?;
        for (i, f) in self.fit_validation_pct.iter().enumerate() {
            finite("pct", f.pct).map_err(|e| e.within(&format!("fit_validation_pct[{i}]")))?;
        }
        for (field, lo, hi) in [
            (
                "pressure_max_kpa",
                self.pressure_min_kpa,
                self.pressure_max_kpa,
            ),
            ("angle_max_deg", self.angle_min_deg, self.angle_max_deg),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return Err(Invalid::new(
                    field,
                    hi,
                    format!("must be finite and >= the minimum {lo}"),
                ));
            }
        }
        Ok(())
    }
}

impl Validate for TransferFunctionEntry {
    fn validate(&self) -> Result<(), Invalid> {
        for (name, e, physical) in [
            ("a1", &self.a1, true),
            ("a0", &self.a0, true),
            ("b0", &self.b0, true),
            ("offset_deg", &self.offset_deg, false),
        ] {
            if physical {
                positive("value", e.value).map_err(|err| err.within(name))?;
            }
            bounds_contain(name, e.ci_low, e.value, e.ci_high)?;
        }
        Ok(())
    }
}

impl Validate for GammaBounds {
    fn validate(&self) -> Result<(), Invalid> {
        let all = [
            ("gamma1", &self.gamma1),
            ("gamma2", &self.gamma2),
            ("gamma3", &self.gamma3),
            ("gamma4", &self.gamma4),
            ("gamma5", &self.gamma5),
        ];
        for (name, b) in all {
            bounded(name, b)?;
            // γ5 = γ4·udz may be 0 (no dead zone); the others divide or scale the control law.
            if name == "gamma5" {
                non_negative("min", b.min).map_err(|e| e.within(name))?;
            } else {
                positive("min", b.min).map_err(|e| e.within(name))?;
            }
        }
        Ok(())
    }
}

impl Validate for ValveEntry {
    fn validate(&self) -> Result<(), Invalid> {
        for (name, b) in [
            ("kv", &self.kv),
            ("udz", &self.udz),
            ("u_min", &self.u_min),
            ("u_sat", &self.u_sat),
        ] {
            bounded(name, b)?;
        }
        positive("min", self.kv.min).map_err(|e| e.within("kv"))?;
        non_negative("min", self.udz.min).map_err(|e| e.within("udz"))?;
        if self.udz.max >= 1.0 {
            return Err(Invalid::new("udz.max", self.udz.max, "must be < 1"));
        }
        in_range("min", self.u_min.min, 0.0, 1.0).map_err(|e| e.within("u_min"))?;
        in_range("max", self.u_sat.max, 0.0, 1.0).map_err(|e| e.within("u_sat"))?;
        for (what, lo, hi) in [
            ("nominal", self.u_min.nominal, self.u_sat.nominal),
            ("min", self.u_min.min, self.u_sat.min),
            ("max", self.u_min.max, self.u_sat.max),
        ] {
            if lo > hi {
                return Err(Invalid::new(
                    format!("u_min.{what}"),
                    lo,
                    format!("must be <= u_sat.{what} = {hi}"),
                ));
            }
        }
        Ok(())
    }
}

impl Validate for PneumaticEntry {
    fn validate(&self) -> Result<(), Invalid> {
        positive("temperature_k", self.temperature_k)?;
        for (name, b) in [
            ("charge_kappa_kpa_m2_kg", &self.charge_kappa_kpa_m2_kg),
            ("exhaust_kappa_kpa_m2_kg", &self.exhaust_kappa_kpa_m2_kg),
        ] {
            bounded(name, b)?;
            positive("min", b.min).map_err(|e| e.within(name))?;
        }
        Ok(())
    }
}

impl Validate for ModelFile {
    fn validate(&self) -> Result<(), Invalid> {
        self.meta.validate().map_err(|e| e.within("meta"))?;
        self.transfer_function
            .validate()
            .map_err(|e| e.within("transfer_function"))?;
        self.gamma.validate().map_err(|e| e.within("gamma"))?;
        self.valve.validate().map_err(|e| e.within("valve"))?;
        self.pneumatic
            .validate()
            .map_err(|e| e.within("pneumatic"))?;
        // γ4 = kv·κ/κ̂ is kv at the nominal.
        if self.gamma.gamma4.nominal != self.valve.kv.nominal {
            return Err(Invalid::new(
                "gamma.gamma4.nominal",
                self.gamma.gamma4.nominal,
                format!("must equal valve.kv.nominal = {}", self.valve.kv.nominal),
            ));
        }
        // The transfer function and γ1..γ3 are the same numbers.
        let tf = &self.transfer_function;
        for (name, g, v) in [
            ("gamma1", &self.gamma.gamma1, tf.a0.value),
            ("gamma2", &self.gamma.gamma2, tf.a1.value),
            ("gamma3", &self.gamma.gamma3, tf.b0.value),
        ] {
            if g.nominal != v {
                return Err(Invalid::new(
                    format!("gamma.{name}.nominal"),
                    g.nominal,
                    format!("must equal the transfer function's value {v}"),
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tests::{TRUTH, TS, multisine, simulate_truth};
    use crate::valve::combine_conditions;
    use crate::{SrivcOptions, ValveCurve, identify};

    /// κ of both valves: 0.49 kPa·m²/kg, within −5 % / +4 % (charge) and ±3 % (exhaust).
    fn pneumatic() -> PneumaticEntry {
        PneumaticEntry {
            temperature_k: 293.15,
            charge_kappa_kpa_m2_kg: Bounded {
                nominal: 0.49,
                min: 0.95 * 0.49,
                max: 1.04 * 0.49,
            },
            exhaust_kappa_kpa_m2_kg: Bounded {
                nominal: 0.49,
                min: 0.97 * 0.49,
                max: 1.03 * 0.49,
            },
        }
    }

    fn temp_path(name: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("frsba-ident-{}-{name}", std::process::id()))
    }

    fn sample_file() -> ModelFile {
        let u = multisine(20, 30.0, 20.0, 90.0);
        let y = simulate_truth(TRUTH, &u);
        let id = identify(&u, &y, TS, &SrivcOptions::default()).unwrap();
        file_of(&id).unwrap()
    }

    fn curve(kv: f64, udz: f64, u_min: f64, u_sat: f64) -> ValveCurve {
        ValveCurve {
            kv,
            udz,
            u_min,
            u_sat,
            rms_residual: 0.0,
            fit_points: 70,
        }
    }

    fn file_of(id: &Identified) -> Result<ModelFile, IdentError> {
        let mut bounds = ParamBounds::point(&id.model);
        bounds.include_model(&TfModel::new(25.0, 380.0, 340.0, 1.0));
        let valve =
            combine_conditions(&[curve(0.98, 0.08, 0.17, 0.90), curve(1.02, 0.10, 0.19, 0.92)])
                .unwrap();
        file_with(id, &bounds, &valve)
    }

    fn file_with(
        id: &Identified,
        bounds: &ParamBounds,
        valve: &ValveCompensation,
    ) -> Result<ModelFile, IdentError> {
        file_with_pneumatic(id, bounds, valve, &pneumatic())
    }

    fn file_with_pneumatic(
        id: &Identified,
        bounds: &ParamBounds,
        valve: &ValveCompensation,
        pneumatic: &PneumaticEntry,
    ) -> Result<ModelFile, IdentError> {
        let u = multisine(20, 30.0, 20.0, 90.0);
        let y = simulate_truth(TRUTH, &u);
        ModelFile::from_identification(
            "2026-05-01T12:00:00Z",
            "synthetic multisine, seed 0",
            id,
            bounds,
            &[NamedFit {
                name: "data1 second half".into(),
                pct: 91.25,
            }],
            &DataRanges::from_records(&u, &y).unwrap(),
            valve,
            pneumatic,
            "srivc.interval_sigmas = 3",
        )
    }

    /// The case: an interval so wide that it reaches below zero (many σ, a short
    /// record) made a file whose own validation refused `gamma.gamma1.min`. Now that end is left
    /// out with a warning that names the setting, and the file is valid and keeps the warning.
    #[test]
    fn an_interval_below_zero_is_left_out_with_a_warning_naming_the_settings() {
        let u = multisine(20, 30.0, 20.0, 90.0);
        let y = simulate_truth(TRUTH, &u);
        let mut id = identify(&u, &y, TS, &SrivcOptions::default()).unwrap();
        assert!(sample_file().meta.warnings.is_empty());
        id.a0.std = 1000.0;
        id.a0.ci_low = id.a0.value - 30.0 * id.a0.std;
        id.a0.ci_high = id.a0.value + 30.0 * id.a0.std;
        let f = file_of(&id).unwrap();
        // The smallest point estimate: the extra point 380 of `file_of`'s bounds.
        assert_eq!(f.gamma.gamma1.min, 380.0);
        assert_eq!(f.gamma.gamma1.max, id.a0.ci_high);
        assert_eq!(
            f.transfer_function.a0.ci_low, id.a0.ci_low,
            "the estimate keeps its CI"
        );
        assert_eq!(f.meta.warnings.len(), 1, "{:?}", f.meta.warnings);
        let w = &f.meta.warnings[0];
        let reach = format!("reaches {:.4}", id.a0.ci_low);
        for part in [
            "gamma.gamma1.min",
            "30.000 σ",
            &reach,
            "380.0000",
            "interval_sigmas = 3",
        ] {
            assert!(w.contains(part), "`{part}` not in: {w}");
        }
        let path = temp_path("clipped.toml");
        f.save(&path).unwrap();
        let back = ModelFile::load(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(back.meta.warnings, f.meta.warnings);
    }

    /// The other case (`gamma.gamma2.min = -0.17: must be a finite number > 0`): a
    /// bound below zero from elsewhere than the estimate's interval — here the caller's — and a
    /// valve bench with a negative dead zone and a kv near zero. Every such bound is clipped to
    /// its physical floor with a warning, and the file is valid.
    #[test]
    fn bounds_below_the_physical_floor_are_clipped_with_a_warning() {
        let u = multisine(20, 30.0, 20.0, 90.0);
        let y = simulate_truth(TRUTH, &u);
        let id = identify(&u, &y, TS, &SrivcOptions::default()).unwrap();
        let mut bounds = ParamBounds::point(&id.model);
        bounds.include_model(&TfModel::new(-0.17, 380.0, 1.0, 1.0));
        // t_close > t_open: the fitted dead zone is negative; one condition's kv ≈ 0.
        let valve = combine_conditions(&[
            curve(0.02, -0.03, 0.12, 0.88),
            curve(1.0, -0.01, 0.13, 0.90),
        ])
        .unwrap();
        // A noisy bench condition widened the exhaust valve's κ interval below zero.
        let mut pn = pneumatic();
        pn.exhaust_kappa_kpa_m2_kg.min = -0.05;
        let f = file_with_pneumatic(&id, &bounds, &valve, &pn).unwrap();
        let floor = |nominal: f64| PHYSICAL_FLOOR_FRACTION * nominal;
        assert_eq!(
            f.pneumatic.exhaust_kappa_kpa_m2_kg.min,
            floor(pn.exhaust_kappa_kpa_m2_kg.nominal)
        );
        assert_eq!(
            f.pneumatic.charge_kappa_kpa_m2_kg,
            pn.charge_kappa_kpa_m2_kg
        );
        assert_eq!(f.gamma.gamma2.min, floor(id.model.a1));
        assert_eq!(f.gamma.gamma3.min, floor(id.model.b0));
        assert_eq!(f.gamma.gamma1.min, 380.0, "above its floor: kept");
        assert_eq!(f.valve.kv.min, floor(valve.kv.mean));
        assert_eq!((f.valve.udz.nominal, f.valve.udz.min), (0.0, 0.0));
        // kv's and κ's floors together would give γ4 a hundredth of its nominal: held at 0.1.
        assert_eq!(f.gamma.gamma4.min, floor(f.gamma.gamma4.nominal));
        assert_eq!((f.gamma.gamma5.nominal, f.gamma.gamma5.min), (0.0, 0.0));
        assert!(f.gamma.gamma5.max >= 0.0);
        let w = &f.meta.warnings;
        assert_eq!(w.len(), 7, "{w:#?}");
        for (field, was) in [
            ("gamma.gamma2.min", "-0.170000"),
            ("gamma.gamma3.min", "1.000000"),
            ("valve.kv.min", "0.020000"),
            ("valve.udz.nominal", "-0.020000"),
            ("valve.udz.min", "-0.030000"),
            ("pneumatic.exhaust_kappa_kpa_m2_kg.min", "-0.050000"),
            ("gamma.gamma4.min", "0.005100"),
        ] {
            assert!(
                w.iter().any(|x| x.starts_with(field) && x.contains(was)),
                "no warning for {field} = {was}: {w:#?}"
            );
        }
        assert!(
            w[0].contains("clipped to") && w[0].contains("0.1 × nominal"),
            "{}",
            w[0]
        );
        // It passes its own validation on the way back in.
        let path = temp_path("floored.toml");
        f.save(&path).unwrap();
        let back = ModelFile::load(&path).unwrap();
        std::fs::remove_file(&path).unwrap();
        assert_eq!(back, f);
        // A nominal of the wrong sign is not an actuator: refused, not clipped.
        let mut bad = id.clone();
        bad.model.a1 = -0.17;
        bad.a1.value = -0.17;
        bad.a1.ci_low = -0.5;
        bad.a1.ci_high = 0.2;
        let err = file_with(&bad, &ParamBounds::point(&bad.model), &valve).unwrap_err();
        assert!(err.to_string().contains("a1"), "{err}");
    }

    #[test]
    fn gammas_follow_eq_10() {
        let f = sample_file();
        let g = f.gamma_nominal();
        // γ4 = kv·κ/κ̂: kv's mean 1.0 at the nominal, bounded by kv's bounds times the wider
        // relative κ bounds of the two valves (0.95 and 1.04).
        assert!((g[3] - 1.0).abs() < 1e-12, "{}", g[3]);
        assert!((g[4] - 0.09).abs() < 1e-12);
        let (lo, hi) = (f.gamma_min(), f.gamma_max());
        assert!((lo[3] - 0.95 * 0.98).abs() < 1e-12, "{}", lo[3]);
        assert!((hi[3] - 1.04 * 1.02).abs() < 1e-12, "{}", hi[3]);
        assert_eq!(f.pneumatic, pneumatic());
        assert!((lo[4] - lo[3] * 0.08).abs() < 1e-6 && (hi[4] - hi[3] * 0.10).abs() < 1e-6);
        // γ1..γ3 = a0, a1, b0; the bounds hold the extra point and the estimate's interval.
        assert_eq!(g[0], f.transfer_function.a0.value);
        assert_eq!(g[1], f.transfer_function.a1.value);
        assert_eq!(g[2], f.transfer_function.b0.value);
        assert_eq!((lo[0], lo[1], lo[2]), (380.0, 25.0, 340.0));
        assert!(hi[0] >= f.transfer_function.a0.ci_high);
        assert!((f.valve.kv.nominal - 1.0).abs() < 1e-12 && f.valve.kv.min == 0.98);
        assert!((f.meta.pressure_min_kpa - 20.0).abs() < 1e-9);
        assert!((f.meta.pressure_max_kpa - 90.0).abs() < 1e-9);
        assert!(f.meta.fit_estimation_pct > 99.9);
        let m = f.nominal_model();
        assert!((m.a0 - 400.0).abs() < 1e-3 && (m.offset_deg - 1.5).abs() < 1e-6);
    }

    /// A file written before the valves' gains were measured: refused, saying what is missing
    /// and what to do, before any complaint about its old fields.
    #[test]
    fn a_file_without_the_pneumatic_section_is_refused_as_such() {
        let text = toml::to_string(&sample_file()).unwrap();
        let mut old: toml::Table = toml::from_str(&text).unwrap();
        old.remove("pneumatic");
        let meta = old["meta"].as_table_mut().unwrap();
        meta.insert("volume_m3".into(), toml::Value::Float(60e-6));
        meta.insert(
            "gamma4_factors".into(),
            toml::Value::try_from([0.6, 1.4]).unwrap(),
        );
        let path = temp_path("old.toml");
        std::fs::write(&path, toml::to_string(&old).unwrap()).unwrap();
        let err = ModelFile::load(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(err.starts_with(&path.display().to_string()), "{err}");
        assert!(
            err.contains("[pneumatic]") && err.contains("identify"),
            "{err}"
        );
    }

    #[test]
    fn save_load_round_trip() {
        let f = sample_file();
        let path = temp_path("roundtrip.toml");
        f.save(&path).unwrap();
        let back = ModelFile::load(&path).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains("[gamma.gamma4]") && text.contains("[[meta.fit_validation_pct]]"));
        assert!(
            text.contains("[pneumatic.charge_kappa_kpa_m2_kg]"),
            "{text}"
        );
        std::fs::remove_file(&path).unwrap();
        assert_eq!(back, f);
    }

    #[test]
    fn bounds_excluding_nominal_name_file_field_and_value() {
        let f = sample_file();
        let text = toml::to_string(&f).unwrap();
        let mut bad: toml::Table = toml::from_str(&text).unwrap();
        let g1 = bad["gamma"]["gamma1"].as_table().unwrap().clone();
        let mut g1 = g1;
        g1.insert("min".into(), toml::Value::Float(410.0));
        g1.insert("max".into(), toml::Value::Float(520.0));
        bad["gamma"]
            .as_table_mut()
            .unwrap()
            .insert("gamma1".into(), g1.into());
        let path = temp_path("bad.toml");
        std::fs::write(&path, toml::to_string(&bad).unwrap()).unwrap();
        let err = ModelFile::load(&path).unwrap_err().to_string();
        std::fs::remove_file(&path).unwrap();
        assert!(err.starts_with(&path.display().to_string()), "{err}");
        assert!(err.contains("field `gamma.gamma1` = [410, 520]"), "{err}");
        assert!(err.contains("nominal value 400"), "{err}");
    }

    #[test]
    fn constructor_rejects_what_load_would_reject() {
        let f = sample_file();
        let mut bad = f.clone();
        bad.valve.udz = Bounded {
            nominal: 0.1,
            min: -0.05,
            max: 0.2,
        };
        assert_eq!(bad.validate().unwrap_err().field, "valve.udz.min");
        let mut bad = f.clone();
        bad.valve.u_min.nominal = 0.95;
        bad.valve.u_min.max = 0.95;
        assert!(bad.validate().unwrap_err().field.starts_with("valve.u_min"));
        let mut bad = f.clone();
        bad.gamma.gamma2.nominal = 26.0; // inside its bounds, but not the transfer function's a1
        assert_eq!(bad.validate().unwrap_err().field, "gamma.gamma2.nominal");
        let mut bad = f.clone();
        bad.pneumatic.exhaust_kappa_kpa_m2_kg.min = 0.0;
        assert_eq!(
            bad.validate().unwrap_err().field,
            "pneumatic.exhaust_kappa_kpa_m2_kg.min"
        );
        let mut bad = f;
        bad.gamma.gamma4.nominal = 1.01;
        assert_eq!(bad.validate().unwrap_err().field, "gamma.gamma4.nominal");
        // Unknown keys are refused at load time.
        let text = format!(
            "{}\n[extra]\nx = 1\n",
            toml::to_string(&sample_file()).unwrap()
        );
        let err = frsba_config::from_str::<ModelFile>(&text, Path::new("m.toml")).unwrap_err();
        assert!(err.to_string().contains("extra"), "{err}");
    }
}
