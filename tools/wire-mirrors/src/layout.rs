//! The compiled layout of every wire type: size, alignment and the iceoryx2 type details from
//! the compiler (`size_of`, `align_of`, `offset_of!`, and `TypeDetail::new`, which is what a Rust
//! service puts into a service's static configuration), field by field, padding included.
//!
//! The field lists below are the one thing written by hand, and the compiler checks them: each
//! list is also an exhaustive pattern of its struct (no `..`), so a field added to, removed from
//! or renamed in `shared/wire/src/types.rs` fails to compile here until the list follows.

use frsba_wire::{
    CoilSample, CommandSample, EpisodeSample, FitSample, Header, LogSample, MeasurementSample,
    ModelWire, RawSample, StopSample, TruthSample, topic,
};
use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};

/// One field as the compiler laid it out.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct FieldLayout {
    pub name: &'static str,
    pub offset: usize,
    pub size: usize,
    pub align: usize,
    /// The field's type as `core::any::type_name` spells it: `u64`, `[[f64; 8]; 2]`,
    /// `frsba_wire::types::Header`.
    pub rust: &'static str,
}

/// One wire type.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize)]
pub struct TypeLayout {
    pub name: &'static str,
    /// The iceoryx2 type name (`#[type_name(…)]`), as a service built for it records it.
    pub type_name: String,
    pub size: usize,
    pub align: usize,
    pub fields: Vec<FieldLayout>,
}

impl TypeLayout {
    pub fn field(&self, name: &str) -> Option<&FieldLayout> {
        self.fields.iter().find(|f| f.name == name)
    }
}

/// The type details iceoryx2 compares when a port opens a service: name, size, alignment.
pub fn type_detail<T: iceoryx2::prelude::ZeroCopySend>() -> (String, usize, usize) {
    let d = TypeDetail::new::<T>(TypeVariant::FixedSize);
    (d.type_name().to_string(), d.size(), d.alignment())
}

macro_rules! wire_layout {
    ($t:ident { $($f:ident),* $(,)? }) => {{
        let v = <$t>::default();
        // Exhaustive: a field of the struct missing from the list is a compile error.
        let $t { $($f: _),* } = v;
        let (type_name, size, align) = type_detail::<$t>();
        debug_assert_eq!((size, align), (size_of::<$t>(), align_of::<$t>()));
        TypeLayout {
            name: stringify!($t),
            type_name,
            size,
            align,
            fields: vec![$(FieldLayout {
                name: stringify!($f),
                offset: core::mem::offset_of!($t, $f),
                size: size_of_val(&v.$f),
                align: align_of_val(&v.$f),
                rust: core::any::type_name_of_val(&v.$f),
            }),*],
        }
    }};
}

/// Every wire type, nested ones (`Header`, `ModelWire`) before the samples that hold them.
pub fn all() -> Vec<TypeLayout> {
    vec![
        wire_layout!(Header {
            seq,
            sample_time_ns,
            episode,
            source_id,
            source_pid,
            stamp_ns,
            pub_seq
        }),
        wire_layout!(RawSample {
            header,
            time_s,
            angle_counts,
            chamber_pressure_counts,
            supply_pressure_counts,
            _pad
        }),
        wire_layout!(TruthSample {
            header,
            time_s,
            angle_deg,
            rate_dps,
            pressure_kpa,
            supply_kpa,
            mass_flow_kg_s,
            valve_open,
            _pad,
            deadline_misses
        }),
        wire_layout!(MeasurementSample {
            header,
            time_s,
            angle_deg,
            rate_dps,
            chamber_kpa,
            supply_kpa
        }),
        wire_layout!(CommandSample {
            header,
            measurement_seq,
            duty,
            desired_pressure_kpa,
            s1,
            s2,
            gamma_hat,
            reference,
            mode,
            _pad
        }),
        wire_layout!(CoilSample {
            header,
            t_start_s,
            t_end_s,
            edge_time_s,
            edge_on,
            initial_on,
            n_edges,
            _pad,
            applied_duty,
            safety_state,
            _pad2
        }),
        wire_layout!(FitSample {
            header,
            time_s,
            pressure_kpa,
            angle_deg,
            model_angle_deg,
            fit_pct,
            record,
            _pad
        }),
        wire_layout!(LogSample {
            header,
            wall_ns,
            level,
            _pad,
            name,
            msg
        }),
        wire_layout!(ModelWire {
            gamma_nominal,
            gamma_min,
            gamma_max,
            offset_deg,
            udz,
            u_min,
            u_sat,
            charge_kappa_kpa_m2_kg,
            exhaust_kappa_kpa_m2_kg,
            temperature_k
        }),
        wire_layout!(EpisodeSample {
            header,
            seed,
            n_samples,
            model,
            pid_gains,
            trajectory,
            kind,
            controller,
            signal,
            bench_valve,
            _pad,
            precharge_samples,
            clock,
            _pad2,
            start_ns,
            signal_range_kpa,
            bench_start_kpa,
            bench_duty,
            bench_span_kpa,
            bench_hold_samples,
            bench_period_samples,
            bench_max_blocks,
            bench_reach_timeout_samples,
            staircase_step_kpa,
            staircase_levels,
            staircase_hold_samples
        }),
        wire_layout!(StopSample { header, reason }),
    ]
}

/// Which type each topic carries (the services' `outbox::<T>(topic)` / `inbox::<T>(topic)`).
pub const TOPIC_TYPES: [(&str, &str); 10] = [
    (topic::EPISODE, "EpisodeSample"),
    (topic::RAW, "RawSample"),
    (topic::TRUTH, "TruthSample"),
    (topic::MEASUREMENT, "MeasurementSample"),
    (topic::COMMAND, "CommandSample"),
    (topic::COILS, "CoilSample"),
    (topic::FIT, "FitSample"),
    (topic::LOG, "LogSample"),
    (topic::BOARD_RAW, "RawSample"),
    (topic::STOP, "StopSample"),
];

/// The user header of every frsba service (none: iceoryx2's `()`).
pub fn user_header_detail() -> (String, usize, usize) {
    type_detail::<()>()
}

/// A field type as the mirrors describe it: the primitive, or the nested struct's name, and
/// the array lengths from the outermost in (`[[f64; 8]; 2]` is `f64` with `[2, 8]`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldType {
    pub element: String,
    pub dims: Vec<usize>,
}

/// Parse `core::any::type_name`'s spelling of a field's type.
pub fn field_type(rust: &str) -> Result<FieldType, String> {
    let mut dims = Vec::new();
    let mut s = rust.trim();
    while let Some(inner) = s.strip_prefix('[').and_then(|r| r.strip_suffix(']')) {
        let (elem, n) = inner
            .rsplit_once(';')
            .ok_or_else(|| format!("`{rust}`: an array type without a length"))?;
        dims.push(
            n.trim()
                .parse()
                .map_err(|_| format!("`{rust}`: array length `{}`", n.trim()))?,
        );
        s = elem.trim();
    }
    let element = s.rsplit("::").next().unwrap_or(s).to_string();
    Ok(FieldType { element, dims })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_sizes_and_type_names_are_the_asserted_ones() {
        let all = all();
        let size = |n: &str| all.iter().find(|t| t.name == n).map(|t| t.size);
        assert_eq!(size("Header"), Some(48));
        assert_eq!(size("CoilSample"), Some(240));
        assert_eq!(size("EpisodeSample"), Some(size_of::<EpisodeSample>()));
        for t in &all {
            assert_eq!(t.type_name, format!("frsba::{}", t.name));
        }
        assert_eq!(user_header_detail(), ("()".to_string(), 0, 1));
    }

    #[test]
    fn field_types_parse_with_their_dimensions() {
        assert_eq!(
            field_type("[[f64; 8]; 2]"),
            Ok(FieldType {
                element: "f64".into(),
                dims: vec![2, 8]
            })
        );
        assert_eq!(
            field_type("frsba_wire::types::Header").unwrap().element,
            "Header"
        );
        assert!(field_type("[u8; x]").is_err());
    }
}
